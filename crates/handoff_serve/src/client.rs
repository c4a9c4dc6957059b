//! A blocking client of the protocol, for robot loops, tests and `handoff serve --check`.
use crate::error::{Result, ServeError};
use crate::protocol::{Metadata, RemoteObservation, Reply, Request, Response};
use handoff_core::Frame;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::time::Duration;
use tungstenite::client::IntoClientRequest;
use tungstenite::handshake::HandshakeError;
use tungstenite::{Message, WebSocket};

/// How long the client waits for a reply before giving up.
const DEFAULT_TIMEOUT: Duration = Duration::from_secs(30);

/// One connection to a policy server.
///
/// ```no_run
/// use handoff_serve::Client;
/// let mut client = Client::connect("127.0.0.1:8000", None)?;
/// println!("{:?} at {} Hz", client.metadata().action_space, client.metadata().control_rate_hz);
/// let image = handoff_core::Frame::black(640, 480);
/// let reply = client.infer(&image, None)?;
/// println!("action {:?}", reply.action);
/// # Ok::<(), handoff_serve::ServeError>(())
/// ```
pub struct Client {
    socket: WebSocket<TcpStream>,
    metadata: Metadata,
}

impl Client {
    /// Connects to `address` (`host:port`), sending `Authorization: Api-Key <key>` where a key
    /// is given, and reads the server's metadata.
    pub fn connect(address: &str, api_key: Option<&str>) -> Result<Client> {
        let stream = tcp(address)?;
        let mut request =
            format!("ws://{address}/")
                .into_client_request()
                .map_err(ServeError::ws(format!(
                    "building the request for {address}"
                )))?;
        if let Some(key) = api_key {
            let value = format!("Api-Key {key}")
                .parse()
                .map_err(|_| ServeError::message("api_key", "is not a valid header value"))?;
            request.headers_mut().insert("authorization", value);
        }
        let (mut socket, _) =
            tungstenite::client::client(request, stream).map_err(handshake_error)?;
        let metadata = Metadata::decode(&receive_binary(&mut socket, "the metadata")?)?;
        Ok(Client { socket, metadata })
    }

    /// What the server said about its policy.
    pub fn metadata(&self) -> &Metadata {
        &self.metadata
    }

    /// The action for `image` (any size) and, where known, the grasp state (-1 closed, +1 open).
    pub fn infer(&mut self, image: &Frame, grasp_state: Option<f32>) -> Result<Reply> {
        let request = Request::Observe(RemoteObservation {
            image: image.clone(),
            grasp_state,
        });
        match self.exchange(&request.encode())? {
            Response::Action(reply) => Ok(reply),
            Response::Reset => Err(ServeError::message(
                "message",
                "a reset reply to an observation",
            )),
        }
    }

    /// Starts a new episode on this connection: the server forgets its previous gripper action.
    pub fn reset(&mut self) -> Result<()> {
        match self.exchange(&Request::Reset.encode())? {
            Response::Reset => Ok(()),
            Response::Action(_) => {
                Err(ServeError::message("message", "an action reply to a reset"))
            }
        }
    }

    /// Sends `bytes` as one binary message and reads the response (for hand-built messages).
    pub fn exchange(&mut self, bytes: &[u8]) -> Result<Response> {
        self.socket
            .send(Message::Binary(bytes.to_vec().into()))
            .map_err(ServeError::ws("sending a message"))?;
        Response::decode(&receive_binary(&mut self.socket, "a reply")?)
    }

    /// How long to wait for each reply (default 30 s).
    pub fn set_timeout(&mut self, timeout: Duration) -> Result<()> {
        self.socket
            .get_ref()
            .set_read_timeout(Some(timeout))
            .map_err(ServeError::io("setting the read timeout"))
    }

    /// Closes the connection politely.
    pub fn close(mut self) -> Result<()> {
        self.socket.close(None).map_err(ServeError::ws("closing"))?;
        loop {
            match self.socket.read() {
                Ok(_) => continue,
                Err(tungstenite::Error::ConnectionClosed) => return Ok(()),
                Err(e) => return Err(ServeError::ws("closing")(e)),
            }
        }
    }
}

/// The next binary message; an error text frame becomes [`ServeError::Refused`].
fn receive_binary(socket: &mut WebSocket<TcpStream>, what: &str) -> Result<Vec<u8>> {
    loop {
        let message = socket
            .read()
            .map_err(ServeError::ws(format!("reading {what}")))?;
        match message {
            Message::Binary(bytes) => return Ok(bytes.to_vec()),
            Message::Text(text) => {
                return Err(ServeError::Refused {
                    text: text.to_string(),
                    close_code: close_code(socket),
                })
            }
            Message::Close(frame) => {
                return Err(ServeError::Refused {
                    text: format!("the connection was closed while waiting for {what}"),
                    close_code: frame.map(|f| f.code.into()),
                })
            }
            _ => continue,
        }
    }
}

/// The code of the close frame that follows an error text.
fn close_code(socket: &mut WebSocket<TcpStream>) -> Option<u16> {
    loop {
        match socket.read() {
            Ok(Message::Close(frame)) => return frame.map(|f| f.code.into()),
            Ok(_) => continue,
            Err(_) => return None,
        }
    }
}

fn tcp(address: &str) -> Result<TcpStream> {
    let addrs: Vec<SocketAddr> = address
        .to_socket_addrs()
        .map_err(ServeError::io(format!("resolving {address}")))?
        .collect();
    let stream = TcpStream::connect(addrs.as_slice())
        .map_err(ServeError::io(format!("connecting to {address}")))?;
    stream
        .set_nodelay(true)
        .and_then(|_| stream.set_read_timeout(Some(DEFAULT_TIMEOUT)))
        .map_err(ServeError::io(format!(
            "configuring the socket to {address}"
        )))?;
    Ok(stream)
}

fn handshake_error(e: HandshakeError<tungstenite::ClientHandshake<TcpStream>>) -> ServeError {
    match e {
        HandshakeError::Failure(tungstenite::Error::Http(response)) => ServeError::Handshake {
            status: response.status().as_u16(),
            body: response
                .body()
                .as_ref()
                .map(|b| String::from_utf8_lossy(b).trim().to_string())
                .unwrap_or_default(),
        },
        HandshakeError::Failure(e) => ServeError::ws("the websocket handshake")(e),
        HandshakeError::Interrupted(_) => ServeError::Io {
            what: "the websocket handshake".into(),
            source: std::io::Error::new(std::io::ErrorKind::WouldBlock, "interrupted"),
        },
    }
}

/// `GET /healthz` on `address`: Ok when the server answers 200.
pub fn health(address: &str) -> Result<()> {
    let mut stream = tcp(address)?;
    let request = format!("GET /healthz HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n");
    stream
        .write_all(request.as_bytes())
        .map_err(ServeError::io(format!("sending GET /healthz to {address}")))?;
    let mut response = String::new();
    stream
        .read_to_string(&mut response)
        .map_err(ServeError::io(format!("reading /healthz of {address}")))?;
    let status = response.split_whitespace().nth(1).unwrap_or("");
    match status {
        "200" => Ok(()),
        _ => Err(ServeError::Handshake {
            status: status.parse().unwrap_or(0),
            body: response,
        }),
    }
}
